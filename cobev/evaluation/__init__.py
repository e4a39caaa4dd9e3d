"""Evaluate: Table 1 of the paper (top-k collision rates, links, bytes). See README.md."""

from cobev.evaluation.collect import CollectConfig, CriticalScenario, collect
from cobev.evaluation.scenario import (
    EvalConfig,
    MethodOutcome,
    ScenarioResult,
    evaluate_scenario,
    model_forecaster,
)
from cobev.evaluation.table1 import PAPER, Row, aggregate, bootstrap_ci, markdown, plot, write_csv

__all__ = [
    "PAPER", "CollectConfig", "CriticalScenario", "EvalConfig", "MethodOutcome", "Row",
    "ScenarioResult", "aggregate", "bootstrap_ci", "collect", "evaluate_scenario", "markdown",
    "model_forecaster", "plot", "write_csv",
]
