"""Evaluate: Table 1 of the paper (top-k collision rates, links, bytes). See README.md."""

from cobev.evaluation.collect import CollectConfig, CriticalScenario, WindowCounts, collect
from cobev.evaluation.scenario import evaluate_scenario
from cobev.evaluation.table1 import (
    PAPER,
    Row,
    aggregate,
    bootstrap_ci,
    markdown,
    plot,
    top_k,
    write_csv,
)

__all__ = [
    "PAPER", "CollectConfig", "CriticalScenario", "Row", "WindowCounts", "aggregate",
    "bootstrap_ci", "collect", "evaluate_scenario", "markdown", "plot", "top_k", "write_csv",
]
